//! The fused dense layer's forward pass: the products, then the bias, the
//! activation and the tangent rows' slopes in one pass.

use std::mem::MaybeUninit;

use super::{
    BLOCK_ROWS, DenseShape, LANES, activate, assume_init, few_inputs, plain, product_into, skinny,
    slope, split_tasks, transpose, transposed,
};
use crate::approximator::Activation;
use crate::foundation::host::Real;
use crate::foundation::parallel::map_tasks;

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
