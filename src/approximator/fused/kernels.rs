//! The fused dense layer on host slices: the products of a block of rows,
//! then one pass over them that adds the bias, applies the activation and, for
//! the tangent rows, multiplies by the activation's slope; and the matching
//! backward. Matrices are row-major.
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
use crate::host::Real;
use crate::parallel::map_tasks;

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
/// for the baseline, and its nested loops then do not vectorise (measured:
/// a SELU pass nearly three times slower).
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

/// The layer's output `[R, outputs]`.
pub fn dense_forward<T: Real>(
    shape: DenseShape,
    activation: Option<Activation>,
    stacked: &[T],
    weight: &[T],
    bias: &[T],
) -> Vec<T> {
    let DenseShape {
        batch,
        inputs,
        outputs,
        tangent,
    } = shape;
    let len = shape.rows() * outputs;
    let weight_t = skinny(shape).then(|| transpose(weight, inputs, outputs));
    let w = match &weight_t {
        Some(t) => transposed(t),
        None => plain(weight),
    };
    let mut out = Vec::with_capacity(len);
    let tasks = split_tasks(
        &mut out.spare_capacity_mut()[..len],
        batch,
        outputs,
        tangent,
    );
    map_tasks(tasks, |task, (values, tangents)| {
        let first = task * BLOCK_ROWS;
        let rows = values.len() / outputs;
        let input_rows = |offset: usize| &stacked[(offset + first) * inputs..];
        if few_inputs(shape) {
            let xdot = if tangent { input_rows(batch) } else { &[] };
            few_inputs_block(
                activation,
                input_rows(0),
                xdot,
                weight,
                bias,
                values,
                tangents,
            );
            return;
        }
        let dims = (rows, inputs, outputs);
        let input = |offset: usize| plain(input_rows(offset));
        let values = product_into(dims, input(0), w, values);
        let tangents: &mut [T] = if tangent {
            product_into(dims, input(batch), w, tangents)
        } else {
            &mut []
        };
        activate_block(activation, bias, values, tangents);
    });
    // SAFETY: the tasks cover every row of `out` and wrote every element of
    // their rows.
    unsafe { out.set_len(len) };
    out
}

vectorized! {
    /// A layer with few inputs (the first, on the state) on a block, row by
    /// row while the row is in L1: `a = s(b + x W)` and, for the tangent rows,
    /// `s'(a) (xdot W)`.
    fn few_inputs_block<'a, T>(
        activation: Option<Activation>,
        x: &'a [T],
        xdot: &'a [T],
        weight: &'a [T],
        bias: &'a [T],
        values: &'a mut [MaybeUninit<T>],
        tangents: &'a mut [MaybeUninit<T>],
    ) {
        let outputs = bias.len();
        let inputs = weight.len() / outputs;
        let mut tangents = tangents.chunks_exact_mut(outputs);
        for (r, row) in values.chunks_exact_mut(outputs).enumerate() {
            let inputs_of = |x: &'a [T]| &x[r * inputs..(r + 1) * inputs];
            affine_row(row, Some(bias), inputs_of(x), weight, |sums, out| {
                for (o, &z) in out.iter_mut().zip(sums) {
                    o.write(activate(activation, z));
                }
            });
            if let Some(t) = tangents.next() {
                // SAFETY: affine_row wrote every element of the row.
                let a = unsafe { assume_init(row) };
                affine_row(t, None, inputs_of(xdot), weight, |sums, out| {
                    for (o, &z) in out.iter_mut().zip(sums) {
                        o.write(z);
                    }
                });
                // SAFETY: affine_row wrote every element of the row.
                for (t, &a) in unsafe { assume_init(t) }.iter_mut().zip(a.iter()) {
                    *t = slope(activation, a) * *t;
                }
            }
        }
    }
}

/// `start + sum_k x_k w_k` (`start` 0 when `None`), `w_k` the rows of `w`,
/// added in the order of `k`, sixteen outputs at a time in a register, so
/// the row is written once: each group's sums are handed to
/// `finish(sums, out)` to be written into the group's elements `out`.
#[inline(always)]
fn affine_row<T: Real>(
    out: &mut [MaybeUninit<T>],
    start: Option<&[T]>,
    x: &[T],
    w: &[T],
    finish: impl Fn(&[T], &mut [MaybeUninit<T>]),
) {
    let outputs = out.len();
    let body = outputs - outputs % LANES;
    let (groups, rest) = out.split_at_mut(body);
    for (group, out) in groups.chunks_exact_mut(LANES).enumerate() {
        let first = group * LANES;
        let mut sums = [T::ZERO; LANES];
        if let Some(start) = start {
            sums.copy_from_slice(&start[first..first + LANES]);
        }
        for (w_row, &xk) in w.chunks_exact(outputs).zip(x) {
            let wk: &[T; LANES] = w_row[first..first + LANES]
                .try_into()
                .expect("a group of LANES");
            for (s, &wk) in sums.iter_mut().zip(wk) {
                *s += xk * wk;
            }
        }
        finish(&sums, out);
    }
    for (i, out) in rest.iter_mut().enumerate() {
        let o = body + i;
        let mut sum = start.map_or(T::ZERO, |start| start[o]);
        for (k, &xk) in x.iter().enumerate() {
            sum += xk * w[k * outputs + o];
        }
        finish(&[sum], std::slice::from_mut(out));
    }
}

vectorized! {
    /// `a = s(z + b)` on a block's batch rows, `adot = s'(a) zdot` on its tangent rows.
    fn activate_block<'a, T>(activation: Option<Activation>, bias: &'a [T], values: &'a mut [T], tangents: &'a mut [T]) {
        for row in values.chunks_exact_mut(bias.len()) {
            for (z, b) in row.iter_mut().zip(bias) {
                *z = activate(activation, *z + *b);
            }
        }
        for (t, a) in tangents.iter_mut().zip(values.iter()) {
            *t = slope(activation, *a) * *t;
        }
    }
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

vectorized! {
    /// `D = g s'` from the output `a`, row by row, with `D`'s column sums.
    fn pre_activation_gradients<'a, T>(
        activation: Option<Activation>,
        outputs: usize,
        a: &'a [T],
        g: &'a [T],
        d: &'a mut [MaybeUninit<T>],
        sums: &'a mut [T],
    ) {
        let rows = a.chunks_exact(outputs).zip(g.chunks_exact(outputs));
        for (d, (a, g)) in d.chunks_exact_mut(outputs).zip(rows) {
            for ((d, &a), &g) in d.iter_mut().zip(a).zip(g) {
                d.write(g * slope(activation, a));
            }
            // SAFETY: the row was written just above.
            add_row(sums, unsafe { assume_init(d) });
        }
    }
}

vectorized! {
    /// `D_h = g_a s' + g_adot zdot s''` and `D_hdot = g_adot s'` of a tangent
    /// layer, row by row, with `D_h`'s column sums (`zdot s''` from the
    /// tangent output `adot`, see [`relative_curvature`]).
    #[allow(clippy::too_many_arguments)]
    fn tangent_pre_activation_gradients<'a, T>(
        activation: Option<Activation>,
        outputs: usize,
        a: &'a [T],
        g: &'a [T],
        gt: &'a [T],
        adot: &'a [T],
        d: &'a mut [MaybeUninit<T>],
        dt: &'a mut [MaybeUninit<T>],
        sums: &'a mut [T],
    ) {
        let rows = d.len() / outputs;
        for r in 0..rows {
            let cells = r * outputs..(r + 1) * outputs;
            let (a, g, gt, adot) = (&a[cells.clone()], &g[cells.clone()], &gt[cells.clone()], &adot[cells.clone()]);
            let (d, dt) = (&mut d[cells.clone()], &mut dt[cells]);
            for i in 0..outputs {
                let s1 = slope(activation, a[i]);
                d[i].write(g[i] * s1 + gt[i] * adot[i] * relative_curvature(activation, a[i]));
                dt[i].write(gt[i] * s1);
            }
            // SAFETY: the row was written just above.
            add_row(sums, unsafe { assume_init(d) });
        }
    }
}

/// Gradients of a layer call, each only when asked for.
pub struct DenseGradients<T> {
    /// Of the stacked input, `[R, inputs]`.
    pub input: Option<Vec<T>>,
    /// Of the weight, `[inputs, outputs]`.
    pub weight: Option<Vec<T>>,
    /// Of the bias, `[1, outputs]`.
    pub bias: Option<Vec<T>>,
}

/// What the backward of a layer call reads: the forward's input, weight and
/// output.
pub struct DenseSaved<'a, T> {
    /// The stacked input.
    pub stacked: &'a [T],
    /// The weight.
    pub weight: &'a [T],
    /// The forward's output (stacked like its input).
    pub output: &'a [T],
}

/// Which gradients to compute: input, weight, bias.
#[derive(Debug, Clone, Copy)]
pub struct Wanted {
    /// Of the stacked input.
    pub input: bool,
    /// Of the weight.
    pub weight: bool,
    /// Of the bias.
    pub bias: bool,
}

/// One task's share of the weight and bias gradients.
type Partial<T> = (Option<Vec<T>>, Option<Vec<T>>);

/// Backward of [`dense_forward`] for the output gradient `grad` `[R, outputs]`.
///
/// With `D` the pre-activation gradient: `D = g s'` for the batch rows of a
/// plain layer; for a tangent layer `D_h = g_a s' + g_adot zdot s''` and
/// `D_hdot = g_adot s'`. Then `d stacked = D W'`, and per task the partial
/// `dW = stacked' D` and `db` (column sums of `D_h`), added in task order.
pub fn dense_backward<T: Real>(
    shape: DenseShape,
    activation: Option<Activation>,
    saved: DenseSaved<'_, T>,
    grad: &[T],
    wanted: Wanted,
) -> DenseGradients<T> {
    let DenseShape {
        batch,
        inputs,
        outputs,
        tangent,
    } = shape;
    let rows = shape.rows();
    // A skinny layer works with `W'` and its weight gradient's transpose
    // (`D' stacked`), so that every product has a small dimension for the direct loops.
    let weight_t = skinny(shape).then(|| transpose(saved.weight, inputs, outputs));
    let mut d = Vec::with_capacity(rows * outputs);
    let mut ds = wanted.input.then(|| Vec::with_capacity(rows * inputs));
    let mut ds_blocks = ds.as_mut().map(|ds: &mut Vec<T>| {
        split_tasks(
            &mut ds.spare_capacity_mut()[..rows * inputs],
            batch,
            inputs,
            tangent,
        )
        .into_iter()
    });
    let tasks: Vec<_> = split_tasks(
        &mut d.spare_capacity_mut()[..rows * outputs],
        batch,
        outputs,
        tangent,
    )
    .into_iter()
    .map(|d| (d, ds_blocks.as_mut().and_then(Iterator::next)))
    .collect();
    let partials: Vec<Partial<T>> = map_tasks(tasks, |task, ((d, dt), ds)| {
        let first = task * BLOCK_ROWS;
        let cells = first * outputs..first * outputs + d.len();
        let a = &saved.output[cells.clone()];
        let g = &grad[cells.clone()];
        let mut bias = if wanted.bias {
            vec![T::ZERO; outputs]
        } else {
            Vec::new()
        };
        if tangent {
            let shift = batch * outputs;
            let tangent_cells = cells.start + shift..cells.end + shift;
            let (gt, adot) = (&grad[tangent_cells.clone()], &saved.output[tangent_cells]);
            tangent_pre_activation_gradients(activation, outputs, a, g, gt, adot, d, dt, &mut bias);
        } else {
            pre_activation_gradients(activation, outputs, a, g, d, &mut bias);
        }
        // SAFETY: the loop above wrote every element of `d` and `dt`.
        let (d, dt) = unsafe { (assume_init(d), assume_init(dt)) };
        let rows = d.len() / outputs;
        let weight = wanted.weight.then(|| {
            let mut dw = Vec::with_capacity(inputs * outputs);
            let input = |offset: usize| &saved.stacked[(offset + first) * inputs..];
            let c = dw.spare_capacity_mut();
            if weight_t.is_some() {
                // dW' = D' stacked, [outputs, inputs].
                let dims = (outputs, rows, inputs);
                let sums = product_into(dims, transposed(d), plain(input(0)), c);
                if tangent {
                    product_add(dims, transposed(dt), plain(input(batch)), sums);
                }
            } else {
                let dims = (inputs, rows, outputs);
                let sums = product_into(dims, transposed(input(0)), plain(d), c);
                if tangent {
                    product_add(dims, transposed(input(batch)), plain(dt), sums);
                }
            }
            // SAFETY: product_into wrote all inputs x outputs elements.
            unsafe { dw.set_len(inputs * outputs) };
            dw
        });
        // The input gradient last, so that it is in cache for the
        // layer below, whose backward reads it next.
        if let Some((dsv, dst)) = ds {
            let w = match &weight_t {
                Some(t) => plain(t),
                None => transposed(saved.weight),
            };
            product_into((rows, outputs, inputs), plain(d), w, dsv);
            if tangent {
                product_into((rows, outputs, inputs), plain(dt), w, dst);
            }
        }
        let bias = wanted.bias.then_some(bias);
        (weight, bias)
    });
    // SAFETY: the tasks cover every row of `ds` and wrote all of its elements.
    if let Some(ds) = ds.as_mut() {
        unsafe { ds.set_len(rows * inputs) };
    }
    let (weights, biases): (Vec<_>, Vec<_>) = partials.into_iter().unzip();
    DenseGradients {
        input: ds,
        weight: wanted.weight.then(|| {
            let sums = add_in_order(weights.into_iter().flatten());
            match weight_t {
                Some(_) => transpose(&sums, outputs, inputs),
                None => sums,
            }
        }),
        bias: wanted
            .bias
            .then(|| add_in_order(biases.into_iter().flatten())),
    }
}

/// `(g s'(a)) W'`: the input gradient of a plain layer from its output `a`,
/// for the value's `dV/dx` where no autodiff graph is wanted.
pub fn dense_input_gradient<T: Real>(
    shape: DenseShape,
    activation: Option<Activation>,
    output: &[T],
    weight: &[T],
    grad: &[T],
) -> Vec<T> {
    assert!(!shape.tangent, "the input gradient is for plain layers");
    dense_backward(
        shape,
        activation,
        DenseSaved {
            stacked: &[],
            weight,
            output,
        },
        grad,
        Wanted {
            input: true,
            weight: false,
            bias: false,
        },
    )
    .input
    .expect("asked for")
}
