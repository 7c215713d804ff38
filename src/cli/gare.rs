//! `tpi gare`: the exact robust controller of a linear experiment, or of a
//! nonlinear plant's linearisation at its operating point.

use clap::Args;
use nalgebra::DMatrix;
use serde_json::json;

use crate::evaluation::hinf::{hinf_norm, output_weight};
use crate::evaluation::{raise_gamma_of, row_major};
use crate::experiment::Experiment;
use crate::foundation::compute::Compute;
use crate::foundation::error::{Error, Result};
use crate::problem::gare::GareSolution;
use crate::problem::gare::dmatrix;
use crate::problem::plant::{self, Linearisation, PlantConfig, linearise};

/// Arguments of `tpi gare`.
#[derive(Debug, Args)]
pub struct GareArgs {
    /// Built-in experiment name (e.g. `aircraft`, `vehicle`) or path to a TOML file. A
    /// nonlinear plant is linearised at its operating point first (`[v_ref, 0, 0, 0, 0]`
    /// and no steering or acceleration for the vehicle).
    #[arg(long, short)]
    experiment: String,
    /// Disturbance attenuation level (default: the experiment's).
    #[arg(long)]
    gamma: Option<f64>,
    /// Print one JSON object with the keys `P`, `theta_star`, `eta_star`, `residual`,
    /// `closed_loop_hinf_norm`
    /// (and `linearised` with `state`, `control`, `A`, `B`, `D` for a nonlinear plant).
    #[arg(long)]
    json: bool,
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| m.row(i).iter().copied().collect())
        .collect()
}

fn print_matrix(name: &str, m: &DMatrix<f64>) {
    println!("{name} =");
    for row in rows(m) {
        println!(
            "  [{}]",
            row.iter()
                .map(|v| format!("{v:>11.6}"))
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
}

/// Solve and print.
pub fn run(args: GareArgs) -> Result<()> {
    // Only the plant: the rest of the file (sized for another plant, say)
    // does not matter here.
    let mut config = Experiment::load_plant(&args.experiment)?;
    if let Some(gamma) = args.gamma {
        config.set_gamma(gamma);
        config.validate().map_err(|(field, what)| {
            Error::input(format!(
                "{} with --gamma: field `{field}`: {what}",
                args.experiment
            ))
        })?;
    }
    let compute = Compute::exact();
    let plant = plant::build(&config, &compute);
    let linearisation = linearise(plant.as_ref(), &compute);
    let linear = config.as_linear().is_some();
    let solution = linearisation.riccati(true).map_err(|e| {
        let hint = raise_gamma_of(&linearisation);
        Error::input(format!(
            "{}: game Riccati equation: {e}{hint}",
            args.experiment
        ))
    })?;
    let norm = loop_norm(&linearisation, &solution);
    if args.json {
        print_json(&linearisation, &solution, linear, norm);
    } else {
        print_text(&args.experiment, &linearisation, &solution, linear);
        println!(
            "closed loop under theta*: |G|_inf from w to z (z'z = e'Qe + v'Rv) = {norm:.6} (gamma = {}; tpi audit measures the attained gain)",
            linearisation.point.gamma
        );
        if linear && matches!(config, PlantConfig::Expression(_)) {
            println!(
                "(the formulas are linear in x, u, w and the cost is quadratic: this is the plant's exact answer)"
            );
        }
    }
    Ok(())
}

/// The H-infinity norm from `w` to `z` of the loop closed by `theta*`.
fn loop_norm(l: &Linearisation, solution: &GareSolution) -> f64 {
    let k = &solution.theta_star;
    hinf_norm(
        &(&l.a + &l.b * k),
        &l.d,
        &output_weight(&dmatrix(&l.point.q), &dmatrix(&l.point.r), k),
    )
}

/// The answer as one JSON object (and the linearisation, for a nonlinear plant).
fn print_json(linearisation: &Linearisation, solution: &GareSolution, linear: bool, norm: f64) {
    let point = &linearisation.point;
    let mut object = json!({
        "P": rows(&solution.p),
        "theta_star": row_major(&solution.theta_star),
        "eta_star": row_major(&solution.eta_star),
        "residual": solution.residual,
        "closed_loop_hinf_norm": norm,
    });
    if !linear {
        object["linearised"] = json!({
            "state": point.state,
            "control": point.control,
            "A": rows(&linearisation.a),
            "B": rows(&linearisation.b),
            "D": rows(&linearisation.d),
        });
    }
    println!("{object}");
}

/// The answer in words (after the linearisation, for a nonlinear plant).
fn print_text(name: &str, linearisation: &Linearisation, solution: &GareSolution, linear: bool) {
    let point = &linearisation.point;
    println!(
        "Game algebraic Riccati equation of `{}` (gamma = {}):",
        name, point.gamma
    );
    // The deviations are written δx, δu: symbols no plant's names can take.
    if !linear {
        println!(
            "  the plant linearised at x_e = {}, u_e = {}, w = 0 (δx = x - x_e, δu = u - u_e):",
            fmt_vec(&point.state),
            fmt_vec(&point.control)
        );
        println!("  d(δx)/dt = A δx + B δu + D w, utility δx'Q δx + δu'R δu - gamma^2 |w|^2\n");
        print_matrix("A", &linearisation.a);
        print_matrix("B", &linearisation.b);
        print_matrix("D", &linearisation.d);
        println!();
    }
    println!("  A'P + PA + Q - P (B R^-1 B' - gamma^-2 D D') P = 0, stabilising solution\n");
    print_matrix("P", &solution.p);
    let (u, w) = if linear {
        ("u = theta* x", "w = eta* x")
    } else {
        ("u = u_e + theta* δx", "w = eta* δx")
    };
    // A gain of one row on one line; of several, as rows.
    let gain = |name: &str, m: &DMatrix<f64>, law: &str| match m.nrows() {
        1 => println!("\n{name} = {}   ({law})", fmt_vec(&row_major(m))),
        _ => {
            println!("\n({law})");
            print_matrix(name, m);
        }
    };
    gain("theta* = -R^-1 B'P", &solution.theta_star, u);
    gain("eta*   = gamma^-2 D'P", &solution.eta_star, w);
    println!(
        "residual |A'P + PA + Q - PSP|_F = {:.3e} (relative {:.3e})",
        solution.residual, solution.relative_residual
    );
}

/// `[a, b, c]` with 6 decimals.
pub fn fmt_vec(v: &[f64]) -> String {
    format!(
        "[{}]",
        v.iter()
            .map(|x| format!("{x:.6}"))
            .collect::<Vec<_>>()
            .join(", ")
    )
}
