//! A plant's input directions `B(x) = dF/du` as ONNX nodes, for the greedy
//! law: a constant matrix for a linear plant, `nonlinear-exact`'s `c(x) =
//! cos(2 x1) + 2`, the small-angle vehicle's slip term, and a formula
//! plant's derivatives in its controls, each written exactly (the library
//! takes differences of `F`, exact for an affine plant up to rounding).

use crate::approximator::{Greedy, GreedyConfig};
use crate::foundation::compute::{BackendKind, Compute, Precision, to_vec};
use crate::foundation::error::{Error, Result};
use crate::problem::plant::{self, PlantConfig, VehicleModel};

use super::formula::{Column, lower};
use super::graph::Graph;

/// `B(x)` on the states `x` `[batch, n]`: entry `[j][i]` is `dF_i/du_j`;
/// an error where the plant's `B(x)` cannot be written (a Rust plant, the
/// full vehicle) or the plant is not affine in its inputs.
pub fn input_directions(g: &mut Graph, plant: &PlantConfig, x: &str) -> Result<Vec<Vec<Column>>> {
    let dims = plant.dims();
    match plant {
        PlantConfig::Linear(p) => Ok((0..dims.m)
            .map(|j| (0..dims.n).map(|i| Column::Number(p.b[i][j])).collect())
            .collect()),
        PlantConfig::NonlinearExact(_) => {
            // c = cos(2 x1) + 2 multiplies u in x2' alone.
            let x1 = g.column(x, 0);
            let twice = g.mul_scalar(&x1, 2.0);
            let cos = g.unary("Cos", &twice);
            let c = g.add_scalar(&cos, 2.0);
            Ok(vec![vec![Column::Number(0.0), Column::Tensor(c)]])
        }
        PlantConfig::Vehicle(p) if p.model == VehicleModel::SmallAngle => {
            // v_x' = a_x - k_f slip_f delta / m + ...,  slip_f = (v_y + a omega_r) / v_x;
            // v_y' = k_f (slip_f - delta) / m + ...;  omega_r' = a k_f (slip_f - delta) / I_zz + ...
            let (vx, vy, om) = (g.column(x, 0), g.column(x, 1), g.column(x, 2));
            let yaw = g.mul_scalar(&om, p.a);
            let sum = g.add(&vy, &yaw);
            let inverse = g.unary("Reciprocal", &vx);
            let slip = g.mul(&sum, &inverse);
            let longitudinal = g.mul_scalar(&slip, -p.k_f / p.m);
            let zero = Column::Number(0.0);
            Ok(vec![
                vec![
                    Column::Tensor(longitudinal),
                    Column::Number(-p.k_f / p.m),
                    Column::Number(-p.a * p.k_f / p.i_zz),
                    zero.clone(),
                    zero.clone(),
                ],
                vec![
                    Column::Number(1.0),
                    zero.clone(),
                    zero.clone(),
                    zero.clone(),
                    zero,
                ],
            ])
        }
        PlantConfig::Vehicle(_) => Err(Error::input(
            "the full vehicle is not affine in its steering: its greedy law with `input = \"state\"` takes Newton steps on H, which are not written as ONNX (`input = \"operating-point\"` is, or train on `model = \"small-angle\"`)",
        )),
        PlantConfig::Expression(p) => {
            let (tape, roots) = p.input_directions().ok_or_else(|| {
                Error::input(
                    "the formula plant is not affine in its inputs: its greedy law with `input = \"state\"` takes Newton steps on H, which are not written as ONNX (`input = \"operating-point\"` is)",
                )
            })?;
            let columns = lower(g, &tape, &roots, x);
            Ok(columns.chunks(dims.n).map(<[Column]>::to_vec).collect())
        }
        PlantConfig::Library(_) => Err(Error::input(
            "the plant is Rust code (`kind = \"library\"`): its B(x) cannot be written as ONNX, so its greedy law cannot (export the value with `--what value`)",
        )),
    }
}

/// `B(x_e)`, entry `[j][i]` = `dF_i/du_j` at the operating point, as
/// constants: what a greedy law with `input = "operating-point"` reads,
/// computed as the library computes it (in `precision`).
pub fn fixed_directions(
    config: &GreedyConfig,
    plant: &PlantConfig,
    precision: Precision,
) -> Result<Vec<Vec<Column>>> {
    let compute = Compute::new(BackendKind::default(), precision);
    let built = plant::build(plant, &compute);
    let greedy = Greedy::new(config, built.as_ref(), &compute)
        .map_err(|e| Error::input(format!("no greedy law to write as ONNX: {e}")))?;
    let b_t = to_vec(greedy.fixed_input().expect("the law reads B(x_e)"));
    let dims = plant.dims();
    Ok((0..dims.m)
        .map(|j| {
            (0..dims.n)
                .map(|i| Column::Number(b_t[i * dims.m + j]))
                .collect()
        })
        .collect())
}
