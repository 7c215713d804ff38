//! The H-infinity norm of a linear closed loop `xdot = A x + D w`, `|z|^2 = x'
//! M x` (`M = C'C`), from `w` to `z`: the largest gain `sup_w |z|_2 / |w|_2`,
//! which the audit's gain search approaches from below as its horizon grows
//! (docs/design.md, "The audit: the controller against its worst disturbance").
//!
//! Bisection on the Hamiltonian matrix `[[A, D D' / g^2], [-M, -A']]`: it has
//! an eigenvalue on the imaginary axis exactly when `g` is at most the norm
//! (Boyd, Balakrishnan and Kabamba 1989); each imaginary eigenvalue `i omega`
//! is a frequency where the gain reaches `g`, and the gain there raises the
//! lower bound (Boyd and Balakrishnan's refinement).

use nalgebra::{Complex, DMatrix, Schur, SymmetricEigen};

/// Relative tolerance of the bisection.
const TOLERANCE: f64 = 1e-10;
/// An eigenvalue within this much of the axis, relative to `|H|`, is on it.
const AXIS_TOL: f64 = 1e-9;
const MAX_ITER: usize = 10_000;

/// The largest real part of `a`'s eigenvalues.
pub fn spectral_abscissa(a: &DMatrix<f64>) -> f64 {
    eigenvalues(a)
        .iter()
        .map(|z| z.re)
        .fold(f64::NEG_INFINITY, f64::max)
}

fn eigenvalues(m: &DMatrix<f64>) -> Vec<Complex<f64>> {
    Schur::try_new(m.clone(), f64::EPSILON, MAX_ITER)
        .map(|s| s.complex_eigenvalues().iter().copied().collect())
        .unwrap_or_else(|| vec![Complex::new(f64::NAN, f64::NAN)])
}

/// The gain at frequency `omega`: the largest singular value of
/// `C (i omega I - A)^-1 D`, from `M = C'C`; infinite at a pole.
pub fn gain_at(a: &DMatrix<f64>, d: &DMatrix<f64>, m: &DMatrix<f64>, omega: f64) -> f64 {
    let n = a.nrows();
    let complex = |x: &DMatrix<f64>| x.map(|v| Complex::new(v, 0.0));
    let shifted =
        DMatrix::<Complex<f64>>::from_diagonal_element(n, n, Complex::new(0.0, omega)) - complex(a);
    let Some(g) = shifted.lu().solve(&complex(d)) else {
        return f64::INFINITY;
    };
    // sigma_max^2 = lambda_max(G* M G), a Hermitian q x q matrix.
    let h = g.adjoint() * complex(m) * &g;
    let h = (h.clone() + h.adjoint()) * Complex::new(0.5, 0.0);
    // Largest eigenvalue of the Hermitian h through its real 2q x 2q form.
    let q = h.nrows();
    let mut real = DMatrix::<f64>::zeros(2 * q, 2 * q);
    for i in 0..q {
        for j in 0..q {
            let z = h[(i, j)];
            real[(i, j)] = z.re;
            real[(i + q, j + q)] = z.re;
            real[(i, j + q)] = -z.im;
            real[(i + q, j)] = z.im;
        }
    }
    let top = SymmetricEigen::new(real)
        .eigenvalues
        .iter()
        .copied()
        .fold(0.0, f64::max);
    top.sqrt()
}

/// The frequencies `omega >= 0` where the gain equals `g` (the Hamiltonian's
/// imaginary eigenvalues); empty when `g` exceeds the norm.
fn crossings(a: &DMatrix<f64>, dd: &DMatrix<f64>, m: &DMatrix<f64>, g: f64) -> Vec<f64> {
    let n = a.nrows();
    let mut h = DMatrix::<f64>::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(a);
    h.view_mut((0, n), (n, n)).copy_from(&(dd / (g * g)));
    h.view_mut((n, 0), (n, n)).copy_from(&(-m));
    h.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    let tol = AXIS_TOL * h.norm().max(1.0);
    let mut omegas: Vec<f64> = eigenvalues(&h)
        .iter()
        .filter(|z| z.re.abs() <= tol)
        .map(|z| z.im.abs())
        .collect();
    omegas.sort_by(f64::total_cmp);
    omegas
}

/// `|G|_inf` of `xdot = A x + D w`, `|z|^2 = x' M x`; infinite when `A` is
/// not Hurwitz.
pub fn hinf_norm(a: &DMatrix<f64>, d: &DMatrix<f64>, m: &DMatrix<f64>) -> f64 {
    if a.iter()
        .chain(d.iter())
        .chain(m.iter())
        .any(|v| !v.is_finite())
    {
        return f64::NAN;
    }
    if spectral_abscissa(a) >= 0.0 {
        return f64::INFINITY;
    }
    let dd = d * d.transpose();
    // A lower bound from the gain at zero and at the poles' frequencies.
    let mut lower = eigenvalues(a)
        .iter()
        .map(|z| z.im.abs())
        .chain([0.0])
        .map(|omega| gain_at(a, d, m, omega))
        .fold(0.0, f64::max);
    if lower == 0.0 {
        return 0.0;
    }
    let mut upper = 2.0 * lower;
    while !crossings(a, &dd, m, upper).is_empty() {
        lower = upper;
        upper *= 2.0;
    }
    for _ in 0..200 {
        if upper - lower <= TOLERANCE * upper {
            break;
        }
        let g = 0.5 * (lower + upper);
        let omegas = crossings(a, &dd, m, g);
        if omegas.is_empty() {
            upper = g;
            continue;
        }
        // The gain between two crossings peaks above g: test the midpoints.
        let mut peaks: Vec<f64> = omegas.clone();
        peaks.extend(omegas.windows(2).map(|w| 0.5 * (w[0] + w[1])));
        let best = peaks
            .iter()
            .map(|&omega| gain_at(a, d, m, omega))
            .fold(g, f64::max);
        lower = best.min(upper);
    }
    0.5 * (lower + upper)
}

/// The closed loop's `M = Q + K' R K`: `z' z = e'Qe + v'Rv` with `v = K e`.
pub fn output_weight(q: &DMatrix<f64>, r: &DMatrix<f64>, k: &DMatrix<f64>) -> DMatrix<f64> {
    q + k.transpose() * r * k
}
