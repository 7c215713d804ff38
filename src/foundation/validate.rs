//! What every settings check shares. A check that fails gives the field
//! (its path in the experiment file, e.g. `plant.R`) and what is expected;
//! the experiment adds the file's name, so the user reads one line.

/// A failed check: the field and what is expected.
pub type Invalid = (String, String);

/// The result of a check (with what it found, e.g. a plant's dimensions).
pub type Check<T = ()> = std::result::Result<T, Invalid>;

/// A failed check of `field`.
pub fn invalid<T>(field: &str, what: impl Into<String>) -> Check<T> {
    Err((field.to_string(), what.into()))
}

/// `value` finite and above zero.
pub fn positive(field: &str, value: f64) -> Check {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err((
            field.to_string(),
            format!("expected a positive number, got {value}"),
        ))
    }
}

/// Check a matrix is `rows x cols` (cols `None`: any common width >= 1) with finite entries.
pub fn matrix(
    field: &str,
    m: &[Vec<f64>],
    rows: usize,
    cols: Option<usize>,
    what: &str,
) -> Check<usize> {
    let width = cols.unwrap_or_else(|| m.first().map_or(0, Vec::len));
    let shape_ok = m.len() == rows && width >= 1 && m.iter().all(|r| r.len() == width);
    if !shape_ok {
        let got_cols = m.first().map_or(0, Vec::len);
        let ragged = if m.iter().any(|r| r.len() != got_cols) {
            " (rows of unequal length)"
        } else {
            ""
        };
        let want_cols = cols.map_or("k (k >= 1)".to_string(), |c| c.to_string());
        return Err((
            field.to_string(),
            format!(
                "expected a {rows} x {want_cols} matrix ({what}), got {} x {got_cols}{ragged}",
                m.len()
            ),
        ));
    }
    if m.iter().flatten().any(|v| !v.is_finite()) {
        return Err((field.to_string(), "expected finite entries".to_string()));
    }
    Ok(width)
}

/// `v` has `n` finite entries (one per state).
pub fn vector(field: &str, v: &[f64], n: usize) -> Check {
    if v.len() != n {
        return Err((
            field.into(),
            format!("expected {n} values (one per state), got {}", v.len()),
        ));
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err((field.into(), "expected finite values".into()));
    }
    Ok(())
}
