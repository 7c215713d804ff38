//! The backward pass of the fused dense layer: the gradients of its input, weight and bias.

use std::mem::MaybeUninit;

use super::{
    BLOCK_ROWS, DenseShape, add_in_order, add_row, assume_init, plain, product_add, product_into,
    relative_curvature, skinny, slope, split_tasks, transpose, transposed,
};
use crate::approximator::Activation;
use crate::foundation::host::Real;
use crate::foundation::parallel::map_tasks;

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
