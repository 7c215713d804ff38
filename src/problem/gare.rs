//! Game algebraic Riccati equation (GARE) of the H-infinity state-feedback problem:
//!
//! ```text
//! A'P + PA + Q - P (B R^-1 B' - gamma^-2 D D') P = 0
//! ```
//!
//! for the plant `xdot = A x + B u + D w`. [`solve`] returns the stabilising, positive
//! semidefinite solution `P` together with the saddle-point gains `u* = theta_star x` and
//! `w* = eta_star x`.
//!
//! Method: the matrix sign function of the Hamiltonian `M = [[A, -S], [-Q, -A']]` by the
//! determinant-scaled Newton iteration, `P` from the stable invariant subspace by least
//! squares, then Newton (Kleinman) refinement. Unlike integrating the Riccati ODE this needs no
//! step size or horizon, converges quadratically, does not care whether `S` is indefinite
//! (which it is for a game), and detects a missing solution (imaginary-axis eigenvalues of `M`)
//! instead of silently drifting.

use std::fmt;

use nalgebra::{DMatrix, DVector, SVD, Schur, SymmetricEigen};

/// Largest state dimension accepted: the refinement solves an `n^2 x n^2` Kronecker system.
pub const MAX_STATES: usize = 30;

/// Sign iteration stops when the relative change of an iterate falls below this.
const SIGN_TOL: f64 = 1e-13;
/// Determinant scaling is switched off once the relative change is below this
/// (scaling only speeds up the early, non-quadratic phase).
const UNSCALE_BELOW: f64 = 1e-2;
/// Once a step changed the iterate by less than this, the next one is at rounding level.
const QUADRATIC_PHASE: f64 = 1e-7;
const SIGN_MAX_ITER: usize = 100;
/// Eigenvalues of `M` with `|Re| <= AXIS_TOL * |M|_F` count as on the imaginary axis.
const AXIS_TOL: f64 = 1e-10;
/// The least-squares system for `P` counts as singular below this reciprocal condition number.
const RCOND_TOL: f64 = 1e-12;
const REFINE_STEPS: usize = 3;
/// A solution with a larger relative residual is reported as a numerical breakdown.
const MAX_RELATIVE_RESIDUAL: f64 = 1e-8;
/// Relative tolerance for symmetry of `Q`, `R` and for semidefiniteness of `Q`, `P`.
const SYM_TOL: f64 = 1e-10;
const PSD_TOL: f64 = 1e-9;
/// Iteration cap handed to nalgebra's eigen/SVD routines (0 would mean "unbounded").
const DECOMP_MAX_ITER: usize = 10_000;

/// The stabilising solution of the GARE and the saddle-point feedback gains.
#[derive(Debug, Clone, PartialEq)]
pub struct GareSolution {
    /// `n x n`, symmetric positive semidefinite.
    pub p: DMatrix<f64>,
    /// `m x n`, `-R^-1 B' P`: the optimal control is `u* = theta_star x`.
    pub theta_star: DMatrix<f64>,
    /// `q x n`, `gamma^-2 D' P`: the worst-case disturbance is `w* = eta_star x`.
    pub eta_star: DMatrix<f64>,
    /// Frobenius norm of the GARE residual at `p`.
    pub residual: f64,
    /// `residual / (|A'P|_F + |PA|_F + |Q|_F + |P S P|_F)`.
    pub relative_residual: f64,
}

/// Why [`solve`] returned no solution.
#[derive(Debug, Clone, PartialEq)]
pub enum GareError {
    /// A matrix has the wrong shape.
    DimensionMismatch {
        matrix: &'static str,
        found: (usize, usize),
        expected: String,
    },
    /// More than [`MAX_STATES`] states.
    TooManyStates { n: usize },
    /// A matrix contains NaN or infinity.
    NonFinite { matrix: &'static str },
    /// `gamma` is not a finite positive number.
    InvalidGamma { gamma: f64 },
    /// `Q` or `R` is not symmetric (relative asymmetry `|X - X'|_F / |X|_F`).
    NotSymmetric {
        matrix: &'static str,
        asymmetry: f64,
    },
    /// `R` is not positive definite (Cholesky failed).
    RNotPositiveDefinite,
    /// `Q` has a negative eigenvalue.
    QNotPositiveSemidefinite { min_eigenvalue: f64 },
    /// The Hamiltonian has eigenvalues on (or numerically at) the imaginary axis.
    ImaginaryAxisEigenvalues {
        gamma: f64,
        smallest_abs_real_part: f64,
    },
    /// The sign iteration, the subspace extraction or the final accuracy check failed,
    /// which happens when `M` is numerically at the imaginary axis.
    NumericalBreakdown { gamma: f64, detail: String },
    /// The solution found does not make `A - S P` Hurwitz.
    NotStabilising { gamma: f64, max_real_part: f64 },
    /// The stabilising solution is indefinite, so `gamma` is not achievable.
    NotPositiveSemidefinite { gamma: f64, min_eigenvalue: f64 },
}

impl fmt::Display for GareError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        const BOUND: &str = "gamma may be below the plant's H-infinity bound \
                             (or (A, B) is not stabilisable)";
        match self {
            Self::DimensionMismatch {
                matrix,
                found: (r, c),
                expected,
            } => write!(f, "matrix {matrix} is {r}x{c}, expected {expected}"),
            Self::TooManyStates { n } => write!(
                f,
                "plant has {n} states; the GARE solver supports at most {MAX_STATES}"
            ),
            Self::NonFinite { matrix } => {
                write!(f, "matrix {matrix} contains NaN or infinite entries")
            }
            Self::InvalidGamma { gamma } => write!(
                f,
                "attenuation level gamma = {gamma} must be finite and greater than 0"
            ),
            Self::NotSymmetric { matrix, asymmetry } => write!(
                f,
                "weight {matrix} is not symmetric (relative asymmetry {asymmetry:.3e})"
            ),
            Self::RNotPositiveDefinite => {
                write!(f, "control weight R is not positive definite")
            }
            Self::QNotPositiveSemidefinite { min_eigenvalue } => write!(
                f,
                "state weight Q is not positive semidefinite (smallest eigenvalue {min_eigenvalue:.3e})"
            ),
            Self::ImaginaryAxisEigenvalues {
                gamma,
                smallest_abs_real_part,
            } => write!(
                f,
                "no stabilising GARE solution for gamma = {gamma}: the Hamiltonian has eigenvalues \
                 on the imaginary axis (smallest |Re| = {smallest_abs_real_part:.3e}); {BOUND}"
            ),
            Self::NumericalBreakdown { gamma, detail } => write!(
                f,
                "no stabilising GARE solution for gamma = {gamma}: {detail}, i.e. the Hamiltonian \
                 is numerically at the imaginary axis; {BOUND}"
            ),
            Self::NotStabilising {
                gamma,
                max_real_part,
            } => write!(
                f,
                "GARE solution for gamma = {gamma} is not stabilising (closed-loop eigenvalue with \
                 real part {max_real_part:.3e}); {BOUND}"
            ),
            Self::NotPositiveSemidefinite {
                gamma,
                min_eigenvalue,
            } => write!(
                f,
                "stabilising GARE solution for gamma = {gamma} is not positive semidefinite \
                 (smallest eigenvalue {min_eigenvalue:.3e}): gamma is below the plant's \
                 H-infinity bound"
            ),
        }
    }
}

impl std::error::Error for GareError {}

/// A matrix given as rows (as experiment files write them).
pub fn dmatrix(rows: &[Vec<f64>]) -> DMatrix<f64> {
    let cols = rows.first().map_or(0, Vec::len);
    DMatrix::from_row_iterator(rows.len(), cols, rows.iter().flatten().copied())
}

/// Solves the GARE for the stabilising, positive semidefinite `P`.
///
/// `a`: `n x n`, `b`: `n x m`, `d`: `n x q`, `q`: `n x n` symmetric PSD, `r`: `m x m` SPD,
/// `gamma > 0`; `1 <= n <=` [`MAX_STATES`]. `m` or `q` may be 0 (`q = 0` gives the LQR
/// Riccati equation). Never panics; every failure is a [`GareError`].
pub fn solve(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    d: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    gamma: f64,
) -> Result<GareSolution, GareError> {
    let n = check_dimensions(a, b, d, q, r)?;
    let (q, r_chol) = checked_weights([a, b, d, q, r], gamma)?;

    // S = B R^-1 B' - gamma^-2 D D'.
    let rinv_bt = r_chol.solve(&b.transpose());
    let g2 = gamma.powi(-2);
    let s = symmetrise(&(b * &rinv_bt - d * d.transpose() * g2));
    let m = hamiltonian(a, &s, &q);
    if m.iter().any(|v| !v.is_finite()) {
        return Err(breakdown(gamma, "overflow forming the Hamiltonian"));
    }
    check_imaginary_axis(&m, gamma)?;

    let w = matrix_sign(m, gamma)?;
    let mut p = stable_subspace(&w, n, gamma)?;
    refine(a, &s, &q, &mut p);
    if p.iter().any(|v| !v.is_finite()) {
        return Err(breakdown(gamma, "the solution overflowed"));
    }

    let (residual, relative_residual) = residuals(a, &s, &q, &p);
    check_solution(a, &s, &p, relative_residual, gamma)?;
    Ok(GareSolution {
        theta_star: -(&rinv_bt * &p),
        eta_star: d.transpose() * &p * g2,
        p,
        residual,
        relative_residual,
    })
}

/// The inputs checked (finite, `gamma > 0`, `Q` symmetric PSD, `R` SPD):
/// `Q` symmetrised and the Cholesky factor of `R`.
fn checked_weights(
    [a, b, d, q, r]: [&DMatrix<f64>; 5],
    gamma: f64,
) -> Result<(DMatrix<f64>, nalgebra::Cholesky<f64, nalgebra::Dyn>), GareError> {
    for (name, x) in [("A", a), ("B", b), ("D", d), ("Q", q), ("R", r)] {
        if x.iter().any(|v| !v.is_finite()) {
            return Err(GareError::NonFinite { matrix: name });
        }
    }
    if !(gamma.is_finite() && gamma > 0.0) {
        return Err(GareError::InvalidGamma { gamma });
    }
    let q = checked_symmetric("Q", q)?;
    let r = checked_symmetric("R", r)?;
    let r_chol = r.cholesky().ok_or(GareError::RNotPositiveDefinite)?;
    let q_min = min_symmetric_eigenvalue(&q)
        .ok_or_else(|| breakdown(gamma, "the eigenvalues of Q did not converge"))?;
    if q_min < -PSD_TOL * q.norm() {
        return Err(GareError::QNotPositiveSemidefinite {
            min_eigenvalue: q_min,
        });
    }
    Ok((q, r_chol))
}

/// `P` solves the equation closely, stabilises `A - S P` and is PSD.
fn check_solution(
    a: &DMatrix<f64>,
    s: &DMatrix<f64>,
    p: &DMatrix<f64>,
    relative_residual: f64,
    gamma: f64,
) -> Result<(), GareError> {
    if relative_residual.is_nan() || relative_residual > MAX_RELATIVE_RESIDUAL {
        return Err(breakdown(
            gamma,
            &format!("relative residual {relative_residual:.3e} is too large"),
        ));
    }
    let max_real_part = Schur::try_new(a - s * p, f64::EPSILON, DECOMP_MAX_ITER)
        .ok_or_else(|| breakdown(gamma, "closed-loop eigenvalues did not converge"))?
        .complex_eigenvalues()
        .iter()
        .map(|z| z.re)
        .fold(f64::NEG_INFINITY, f64::max);
    if max_real_part >= 0.0 {
        return Err(GareError::NotStabilising {
            gamma,
            max_real_part,
        });
    }
    let p_min = min_symmetric_eigenvalue(p)
        .ok_or_else(|| breakdown(gamma, "the eigenvalues of P did not converge"))?;
    if p_min < -PSD_TOL * p.norm() {
        return Err(GareError::NotPositiveSemidefinite {
            gamma,
            min_eigenvalue: p_min,
        });
    }
    Ok(())
}

/// Returns `n` after checking every shape against `A`.
fn check_dimensions(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    d: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<usize, GareError> {
    let mismatch = |matrix, x: &DMatrix<f64>, expected: String| GareError::DimensionMismatch {
        matrix,
        found: x.shape(),
        expected,
    };
    let n = a.nrows();
    if n == 0 || a.ncols() != n {
        return Err(mismatch("A", a, "square and non-empty".into()));
    }
    if n > MAX_STATES {
        return Err(GareError::TooManyStates { n });
    }
    if b.nrows() != n {
        return Err(mismatch("B", b, format!("{n} rows (one per state)")));
    }
    if d.nrows() != n {
        return Err(mismatch("D", d, format!("{n} rows (one per state)")));
    }
    if q.shape() != (n, n) {
        return Err(mismatch("Q", q, format!("{n}x{n} (states x states)")));
    }
    let m = b.ncols();
    if r.shape() != (m, m) {
        return Err(mismatch("R", r, format!("{m}x{m} (controls x controls)")));
    }
    Ok(n)
}

fn breakdown(gamma: f64, detail: &str) -> GareError {
    GareError::NumericalBreakdown {
        gamma,
        detail: detail.to_owned(),
    }
}

fn symmetrise(x: &DMatrix<f64>) -> DMatrix<f64> {
    (x + x.transpose()) * 0.5
}

/// Symmetrised copy of a weight that must be symmetric up to rounding.
fn checked_symmetric(name: &'static str, x: &DMatrix<f64>) -> Result<DMatrix<f64>, GareError> {
    let asymmetry = (x - x.transpose()).norm() / x.norm().max(f64::MIN_POSITIVE);
    if asymmetry > SYM_TOL {
        return Err(GareError::NotSymmetric {
            matrix: name,
            asymmetry,
        });
    }
    Ok(symmetrise(x))
}

fn min_symmetric_eigenvalue(x: &DMatrix<f64>) -> Option<f64> {
    SymmetricEigen::try_new(x.clone(), f64::EPSILON, DECOMP_MAX_ITER).map(|e| e.eigenvalues.min())
}

/// `M = [[A, -S], [-Q, -A']]`; its stable invariant subspace is `range [I; P]`.
fn hamiltonian(a: &DMatrix<f64>, s: &DMatrix<f64>, q: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    let mut m = DMatrix::zeros(2 * n, 2 * n);
    m.view_mut((0, 0), (n, n)).copy_from(a);
    m.view_mut((0, n), (n, n)).copy_from(&(-s));
    m.view_mut((n, 0), (n, n)).copy_from(&(-q));
    m.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    m
}

/// Cheap early exit with a clear message: eigenvalues of `M` at the imaginary axis mean
/// there is no stabilising solution.
fn check_imaginary_axis(m: &DMatrix<f64>, gamma: f64) -> Result<(), GareError> {
    let smallest_abs_real_part = Schur::try_new(m.clone(), f64::EPSILON, DECOMP_MAX_ITER)
        .ok_or_else(|| breakdown(gamma, "eigenvalues of the Hamiltonian did not converge"))?
        .complex_eigenvalues()
        .iter()
        .map(|z| z.re.abs())
        .fold(f64::INFINITY, f64::min);
    if smallest_abs_real_part <= AXIS_TOL * m.norm() {
        return Err(GareError::ImaginaryAxisEigenvalues {
            gamma,
            smallest_abs_real_part,
        });
    }
    Ok(())
}

/// Matrix sign function by the scaled Newton iteration `Z <- (c Z + (c Z)^-1) / 2`,
/// `c = |det Z|^(-1/dim)`. Determinant scaling equalises the eigenvalue moduli so the slow
/// initial phase takes few steps; near convergence it is dropped to keep quadratic
/// convergence.
fn matrix_sign(mut z: DMatrix<f64>, gamma: f64) -> Result<DMatrix<f64>, GareError> {
    let dim = z.nrows() as f64;
    let mut scaling = true;
    let mut prev_change = f64::INFINITY;
    for _ in 0..SIGN_MAX_ITER {
        let lu = z.clone().lu();
        let inv = lu
            .try_inverse()
            .ok_or_else(|| breakdown(gamma, "a sign-iteration iterate is singular"))?;
        let c = if scaling {
            let log_det: f64 = lu.u().diagonal().iter().map(|u| u.abs().ln()).sum();
            (-log_det / dim).exp()
        } else {
            1.0
        };
        let next = (&z * c + inv / c) * 0.5;
        if next.iter().any(|v| !v.is_finite()) {
            break;
        }
        let change = (&next - &z).norm() / next.norm();
        z = next;
        if change <= SIGN_TOL
            || (!scaling && prev_change <= QUADRATIC_PHASE && change <= prev_change)
        {
            return Ok(z);
        }
        if change < UNSCALE_BELOW {
            scaling = false;
        }
        prev_change = change;
    }
    Err(breakdown(
        gamma,
        "the matrix-sign iteration did not converge",
    ))
}

/// With `W = sign(M)`, `W + I` annihilates the stable subspace `[I; P]`, so
/// `[W12; W22 + I] P = -[W11 + I; W21]`, solved in least squares by SVD.
fn stable_subspace(w: &DMatrix<f64>, n: usize, gamma: f64) -> Result<DMatrix<f64>, GareError> {
    let mut lhs = DMatrix::zeros(2 * n, n);
    let mut rhs = DMatrix::zeros(2 * n, n);
    lhs.copy_from(&w.view((0, n), (2 * n, n)));
    rhs.copy_from(&(-w.view((0, 0), (2 * n, n))));
    for i in 0..n {
        lhs[(n + i, i)] += 1.0;
        rhs[(i, i)] -= 1.0;
    }
    let svd = SVD::try_new(lhs, true, true, f64::EPSILON, DECOMP_MAX_ITER)
        .ok_or_else(|| breakdown(gamma, "the stable-subspace SVD did not converge"))?;
    let sv = &svd.singular_values;
    if sv.min() <= RCOND_TOL * sv.max() {
        return Err(breakdown(
            gamma,
            "the stable invariant subspace is not of the form [I; P]",
        ));
    }
    let p = svd.solve(&rhs, 0.0).map_err(|e| breakdown(gamma, e))?;
    Ok(symmetrise(&p))
}

/// `A'P + PA + Q - P S P`.
fn residual_matrix(
    a: &DMatrix<f64>,
    s: &DMatrix<f64>,
    q: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> DMatrix<f64> {
    a.transpose() * p + p * a + q - p * s * p
}

/// Absolute and relative Frobenius residual.
fn residuals(a: &DMatrix<f64>, s: &DMatrix<f64>, q: &DMatrix<f64>, p: &DMatrix<f64>) -> (f64, f64) {
    let residual = residual_matrix(a, s, q, p).norm();
    let scale = (a.transpose() * p).norm() + (p * a).norm() + q.norm() + (p * s * p).norm();
    let relative = if scale > 0.0 {
        residual / scale
    } else {
        residual
    };
    (residual, relative)
}

/// Newton (Kleinman) steps `Ac'X + X Ac = -Res(P)`, `Ac = A - S P`, `P <- P + X`: each step
/// squares the error, removing the rounding left by the sign function. A step is kept only
/// if it lowers the residual.
fn refine(a: &DMatrix<f64>, s: &DMatrix<f64>, q: &DMatrix<f64>, p: &mut DMatrix<f64>) {
    let n = a.nrows();
    let mut res = residual_matrix(a, s, q, p);
    let mut res_norm = res.norm();
    for _ in 0..REFINE_STEPS {
        if res_norm == 0.0 {
            return;
        }
        let ac = a - s * &*p;
        // Column-major vec: vec(Ac'X) = (I kron Ac') vec X, vec(X Ac) = (Ac' kron I) vec X.
        let mut k = DMatrix::zeros(n * n, n * n);
        for j in 0..n {
            for i in 0..n {
                for l in 0..n {
                    k[(i + j * n, l + j * n)] += ac[(l, i)];
                    k[(i + j * n, i + l * n)] += ac[(l, j)];
                }
            }
        }
        let rhs = -DVector::from_column_slice(res.as_slice());
        let Some(x) = k.lu().solve(&rhs) else { return };
        let candidate = symmetrise(&(&*p + DMatrix::from_column_slice(n, n, x.as_slice())));
        let cand_res = residual_matrix(a, s, q, &candidate);
        let cand_norm = cand_res.norm();
        if cand_norm.is_nan() || cand_norm >= res_norm {
            return;
        }
        *p = candidate;
        res = cand_res;
        res_norm = cand_norm;
    }
}
