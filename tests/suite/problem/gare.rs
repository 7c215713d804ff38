//! Integration tests of the GARE solver through the public API.

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tpi::problem::gare::{GareError, GareSolution, solve};

struct Plant {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    d: DMatrix<f64>,
    q: DMatrix<f64>,
    r: DMatrix<f64>,
}

impl Plant {
    fn solve(&self, gamma: f64) -> Result<GareSolution, GareError> {
        solve(&self.a, &self.b, &self.d, &self.q, &self.r, gamma)
    }
}

fn f16() -> Plant {
    Plant {
        a: DMatrix::from_row_slice(
            3,
            3,
            &[
                -1.01887, 0.90506, -0.00215, 0.82225, -1.07741, -0.17555, 0.0, 0.0, -1.0,
            ],
        ),
        b: DMatrix::from_column_slice(3, 1, &[0.0, 0.0, 1.0]),
        d: DMatrix::from_column_slice(3, 1, &[1.0, 0.0, 0.0]),
        q: DMatrix::identity(3, 3),
        r: DMatrix::identity(1, 1),
    }
}

fn assert_close(name: &str, got: &DMatrix<f64>, want: &DMatrix<f64>, tol: f64) {
    assert_eq!(got.shape(), want.shape(), "{name}: shape");
    let err = (got - want).abs().max();
    assert!(
        err <= tol,
        "{name}: max error {err:.3e} > {tol:.1e}\n got {got}\nwant {want}"
    );
}

fn s_matrix(p: &Plant, gamma: f64) -> DMatrix<f64> {
    let rinv = p.r.clone().try_inverse().unwrap();
    &p.b * rinv * p.b.transpose() - &p.d * p.d.transpose() / (gamma * gamma)
}

/// Checks everything a caller relies on, independently of the solver's own checks.
fn assert_valid(plant: &Plant, gamma: f64, sol: &GareSolution, ctx: &str) {
    let p = &sol.p;
    let s = s_matrix(plant, gamma);
    let res = plant.a.transpose() * p + p * &plant.a + &plant.q - p * &s * p;
    let scale = (plant.a.transpose() * p).norm()
        + (p * &plant.a).norm()
        + plant.q.norm()
        + (p * &s * p).norm();
    let rel = res.norm() / scale;
    assert!(rel < 1e-9, "{ctx}: relative residual {rel:.3e}");
    assert!(
        sol.relative_residual < 1e-9,
        "{ctx}: reported relative residual {:.3e}",
        sol.relative_residual
    );
    assert!(
        (sol.residual - res.norm()).abs() <= 1e-6 * scale,
        "{ctx}: reported residual {} vs {}",
        sol.residual,
        res.norm()
    );
    let asym = (p - p.transpose()).norm() / p.norm();
    assert!(asym <= 1e-10, "{ctx}: P asymmetry {asym:.3e}");
    let max_re = (&plant.a - &s * p)
        .complex_eigenvalues()
        .iter()
        .map(|z| z.re)
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(max_re < 0.0, "{ctx}: closed loop not Hurwitz ({max_re})");
    let eig = p.symmetric_eigenvalues();
    assert!(
        eig.min() >= -1e-9 * eig.amax(),
        "{ctx}: P not PSD, eigenvalues {eig}"
    );
    let rinv = plant.r.clone().try_inverse().unwrap();
    assert_close(
        &format!("{ctx}: theta*"),
        &sol.theta_star,
        &(-(rinv * plant.b.transpose() * p)),
        1e-9 * (1.0 + p.norm()),
    );
    assert_close(
        &format!("{ctx}: eta*"),
        &sol.eta_star,
        &(plant.d.transpose() * p / (gamma * gamma)),
        1e-9 * (1.0 + p.norm()),
    );
}

#[test]
fn f16_aircraft_matches_published_solution() {
    let plant = f16();
    let sol = plant.solve(5.0).expect("F-16 at gamma = 5 is solvable");
    let p_ref = DMatrix::from_row_slice(
        3,
        3,
        &[
            1.657267, 1.395437, -0.166065, 1.395437, 1.657339, -0.180362, -0.166065, -0.180362,
            0.437060,
        ],
    );
    assert_close("P", &sol.p, &p_ref, 5e-7);
    assert_close(
        "theta*",
        &sol.theta_star,
        &DMatrix::from_row_slice(1, 3, &[0.166065, 0.180362, -0.437060]),
        5e-7,
    );
    assert_close(
        "eta*",
        &sol.eta_star,
        &DMatrix::from_row_slice(1, 3, &[0.066291, 0.055817, -0.006643]),
        5e-7,
    );
    assert_valid(&plant, 5.0, &sol, "F-16");
}

/// Scalar plant: `2 a p + q - s p^2 = 0`, stabilising root `p = (a + sqrt(a^2 + s q)) / s`.
#[test]
fn scalar_game_matches_closed_form() {
    let (a, b, d, q, r, gamma) = (0.7_f64, 1.3_f64, 0.8_f64, 2.0_f64, 0.5_f64, 2.0_f64);
    let s = b * b / r - d * d / (gamma * gamma);
    let p_exact = (a + (a * a + s * q).sqrt()) / s;
    let m = |x: f64| DMatrix::from_element(1, 1, x);
    let sol = solve(&m(a), &m(b), &m(d), &m(q), &m(r), gamma).unwrap();
    assert!((sol.p[(0, 0)] - p_exact).abs() <= 1e-12 * p_exact);
    assert!((sol.theta_star[(0, 0)] + b / r * p_exact).abs() <= 1e-12 * p_exact);
    assert!((sol.eta_star[(0, 0)] - d / (gamma * gamma) * p_exact).abs() <= 1e-12 * p_exact);
}

/// Unstable scalar plant `a = b = d = q = r = 1`: `s = 1 - gamma^-2` vanishes at the bound
/// gamma = 1, where `P` blows up (the stable subspace is no graph `[I; P]`); below it the
/// stabilising root is negative.
#[test]
fn scalar_game_below_bound_is_not_psd() {
    let one = DMatrix::from_element(1, 1, 1.0);
    let ok = solve(&one, &one, &one, &one, &one, 1.1).unwrap();
    let s: f64 = 1.0 - 1.0 / 1.21;
    assert!((ok.p[(0, 0)] - (1.0 + (1.0 + s).sqrt()) / s).abs() <= 1e-12 * ok.p[(0, 0)]);
    let at_bound = solve(&one, &one, &one, &one, &one, 1.0).unwrap_err();
    assert!(
        matches!(at_bound, GareError::NumericalBreakdown { .. }),
        "{at_bound:?}"
    );
    let below = solve(&one, &one, &one, &one, &one, 0.9).unwrap_err();
    match &below {
        GareError::NotPositiveSemidefinite { min_eigenvalue, .. } => {
            let s: f64 = 1.0 - 1.0 / 0.81;
            let exact = (1.0 + (1.0 + s).sqrt()) / s;
            assert!((min_eigenvalue - exact).abs() <= 1e-10 * exact.abs());
        }
        other => panic!("expected NotPositiveSemidefinite, got {other:?}"),
    }
    for e in [at_bound, below] {
        assert!(e.to_string().contains("H-infinity bound"), "{e}");
    }
}

fn random_matrix(rng: &mut ChaCha8Rng, rows: usize, cols: usize, scale: f64) -> DMatrix<f64> {
    DMatrix::from_fn(rows, cols, |_, _| scale * rng.random_range(-1.0..1.0))
}

fn random_plant(rng: &mut ChaCha8Rng, n: usize, m: usize, q: usize) -> Plant {
    let c = random_matrix(rng, n, n, 1.0);
    let e = random_matrix(rng, m, m, 1.0);
    Plant {
        a: random_matrix(rng, n, n, 2.0 / (n as f64).sqrt()),
        b: random_matrix(rng, n, m, 1.0),
        d: random_matrix(rng, n, q, 1.0),
        q: c.transpose() * &c + DMatrix::identity(n, n) * 0.1,
        r: e.transpose() * &e + DMatrix::identity(m, m) * 0.5,
    }
}

#[test]
fn random_plants_give_stabilising_psd_solutions() {
    let mut cases = 0;
    for n in 1..=8 {
        for (m, q) in [(1, 1), (2, 3), (3, 2)] {
            for seed in 0..4 {
                let mut rng = ChaCha8Rng::seed_from_u64(1000 * n as u64 + 10 * m as u64 + seed);
                let plant = random_plant(&mut rng, n, m, q);
                let mut gamma = 10.0;
                let sol = loop {
                    match plant.solve(gamma) {
                        Ok(sol) => break sol,
                        Err(e) if gamma < 1e4 => {
                            assert!(e.to_string().contains("gamma"), "{e}");
                            gamma *= 2.0;
                        }
                        Err(e) => panic!("n={n} m={m} q={q} seed={seed}: {e}"),
                    }
                };
                assert_valid(
                    &plant,
                    gamma,
                    &sol,
                    &format!("n={n} m={m} q={q} seed={seed}"),
                );
                cases += 1;
            }
        }
    }
    assert_eq!(cases, 8 * 3 * 4);
}

/// Near the H-infinity bound the solution must still be correct, or the call must fail.
#[test]
fn bisection_towards_bound_never_returns_a_bad_solution() {
    let plant = f16();
    let (mut lo, mut hi) = (0.1, 5.0);
    assert!(plant.solve(lo).is_err());
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        match plant.solve(mid) {
            Ok(sol) => {
                assert_valid(&plant, mid, &sol, &format!("gamma={mid}"));
                // Newton refinement keeps the residual at rounding level even here.
                assert!(sol.relative_residual < 1e-13, "{}", sol.relative_residual);
                hi = mid;
            }
            Err(e) => {
                assert!(e.to_string().contains("gamma"), "{e}");
                lo = mid;
            }
        }
    }
    assert!(hi > 0.1 && hi < 5.0, "bound estimate {hi}");
}

#[test]
fn large_gamma_matches_lqr() {
    for seed in 0..5 {
        let mut rng = ChaCha8Rng::seed_from_u64(77 + seed);
        let plant = random_plant(&mut rng, 5, 2, 2);
        let game = plant.solve(1e8).unwrap();
        let lqr_plant = Plant {
            d: DMatrix::zeros(5, 0),
            ..random_plant(&mut ChaCha8Rng::seed_from_u64(77 + seed), 5, 2, 2)
        };
        let lqr = lqr_plant.solve(1.0).unwrap();
        assert_valid(&lqr_plant, 1.0, &lqr, "LQR");
        assert_eq!(lqr.eta_star.shape(), (0, 5));
        assert_close("P", &game.p, &lqr.p, 1e-9 * lqr.p.norm());
    }
}

#[test]
fn gamma_below_bound_is_an_error_naming_gamma() {
    let err = f16().solve(0.1).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("gamma = 0.1"), "{msg}");
    assert!(msg.contains("H-infinity bound"), "{msg}");
}

#[test]
fn bad_shapes_are_errors() {
    let p = f16();
    let cases: [(&str, Result<GareSolution, GareError>); 6] = [
        (
            "A",
            solve(&DMatrix::zeros(3, 2), &p.b, &p.d, &p.q, &p.r, 5.0),
        ),
        (
            "A",
            solve(&DMatrix::zeros(0, 0), &p.b, &p.d, &p.q, &p.r, 5.0),
        ),
        (
            "B",
            solve(&p.a, &DMatrix::zeros(2, 1), &p.d, &p.q, &p.r, 5.0),
        ),
        (
            "D",
            solve(&p.a, &p.b, &DMatrix::zeros(4, 1), &p.q, &p.r, 5.0),
        ),
        (
            "Q",
            solve(&p.a, &p.b, &p.d, &DMatrix::identity(2, 2), &p.r, 5.0),
        ),
        (
            "R",
            solve(&p.a, &p.b, &p.d, &p.q, &DMatrix::identity(2, 2), 5.0),
        ),
    ];
    for (name, result) in cases {
        match result {
            Err(e @ GareError::DimensionMismatch { matrix, .. }) => {
                assert_eq!(matrix, name);
                assert!(e.to_string().contains(name), "{e}");
            }
            other => panic!("{name}: expected DimensionMismatch, got {other:?}"),
        }
    }
    let big = DMatrix::<f64>::identity(31, 31);
    let col = DMatrix::zeros(31, 1);
    assert!(matches!(
        solve(&-&big, &col, &col, &big, &p.r, 5.0),
        Err(GareError::TooManyStates { n: 31 })
    ));
}

#[test]
fn invalid_values_are_errors() {
    let p = f16();
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut a = p.a.clone();
        a[(1, 2)] = bad;
        assert!(matches!(
            solve(&a, &p.b, &p.d, &p.q, &p.r, 5.0),
            Err(GareError::NonFinite { matrix: "A" })
        ));
        let mut q = p.q.clone();
        q[(0, 0)] = bad;
        assert!(matches!(
            solve(&p.a, &p.b, &p.d, &q, &p.r, 5.0),
            Err(GareError::NonFinite { matrix: "Q" })
        ));
    }
    for gamma in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            p.solve(gamma),
            Err(GareError::InvalidGamma { .. })
        ));
    }
    assert!(matches!(
        solve(
            &p.a,
            &p.b,
            &p.d,
            &p.q,
            &DMatrix::from_element(1, 1, -1.0),
            5.0
        ),
        Err(GareError::RNotPositiveDefinite)
    ));
    let mut q = p.q.clone();
    q[(0, 1)] = 0.5;
    assert!(matches!(
        solve(&p.a, &p.b, &p.d, &q, &p.r, 5.0),
        Err(GareError::NotSymmetric { matrix: "Q", .. })
    ));
    let q = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&[1.0, -1.0, 1.0]));
    assert!(matches!(
        solve(&p.a, &p.b, &p.d, &q, &p.r, 5.0),
        Err(GareError::QNotPositiveSemidefinite { .. })
    ));
}

/// Degenerate and extreme inputs must give `Ok` or `Err`, never a panic or a hang.
#[test]
fn extreme_inputs_do_not_panic() {
    let p = f16();
    let zero3 = DMatrix::<f64>::zeros(3, 3);
    let zero_col = DMatrix::<f64>::zeros(3, 1);
    // No input, no disturbance, marginally stable plant: no stabilising solution.
    assert!(solve(&zero3, &zero_col, &zero_col, &p.q, &p.r, 1.0).is_err());
    // Stable plant, zero weight: P = 0.
    let sol = solve(&-DMatrix::identity(3, 3), &p.b, &p.d, &zero3, &p.r, 1.0).unwrap();
    assert_eq!(sol.p.norm(), 0.0);
    // Scaled to the edge of f64: refused, or a solution that is one (finite,
    // symmetric, its residual small against the equation's terms).
    for scale in [1e-300, 1e-150, 1e150, 1e300] {
        for (what, result) in [
            ("A", solve(&(&p.a * scale), &p.b, &p.d, &p.q, &p.r, 5.0)),
            ("B", solve(&p.a, &(&p.b * scale), &p.d, &p.q, &p.r, 5.0)),
            ("Q", solve(&p.a, &p.b, &p.d, &(&p.q * scale), &p.r, 5.0)),
            ("R", solve(&p.a, &p.b, &p.d, &p.q, &(&p.r * scale), 5.0)),
            ("gamma", p.solve(scale)),
        ] {
            if let Ok(sol) = result {
                let finite = sol.p.iter().all(|v| v.is_finite());
                let asymmetry = (&sol.p - sol.p.transpose()).norm();
                assert!(
                    finite && asymmetry <= 1e-9 * sol.p.norm() && sol.relative_residual < 1e-6,
                    "{what} x {scale:e}: P {} with relative residual {:e}",
                    sol.p,
                    sol.relative_residual
                );
            }
        }
    }
    // Uncontrollable unstable mode: not stabilisable.
    let a = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -1.0]);
    let b = DMatrix::from_column_slice(2, 1, &[0.0, 1.0]);
    let e = solve(
        &a,
        &b,
        &DMatrix::zeros(2, 1),
        &DMatrix::identity(2, 2),
        &p.r,
        1.0,
    );
    assert!(e.is_err(), "{e:?}");
}
