//! Numbers as a person reads them: a few significant digits, plain where
//! the magnitude allows, scientific only where it does not.

/// `v` to `digits` significant digits: `-14.4645`, `0.000123457`,
/// `9.39618e11`; trailing zeros dropped; `inf`, `-inf`, `nan`.
pub fn significant(v: f64, digits: usize) -> String {
    if !v.is_finite() {
        return match v {
            v if v > 0.0 => "inf".into(),
            v if v < 0.0 => "-inf".into(),
            _ => "nan".into(),
        };
    }
    if v == 0.0 {
        return "0".into();
    }
    let digits = digits.max(1);
    let exponent = v.abs().log10().floor() as i32;
    if (-4..7).contains(&exponent) {
        let decimals = (digits as i32 - 1 - exponent).max(0) as usize;
        trim(format!("{v:.decimals$}"))
    } else {
        let text = format!("{v:.*e}", digits - 1);
        match text.split_once('e') {
            Some((mantissa, power)) => format!("{}e{power}", trim(mantissa.to_string())),
            None => text,
        }
    }
}

/// `1.2300` as `1.23`, `4.000` as `4`.
fn trim(text: String) -> String {
    match text.contains('.') {
        true => text.trim_end_matches('0').trim_end_matches('.').to_string(),
        false => text,
    }
}

#[cfg(test)]
mod tests {
    use super::significant;

    #[test]
    fn reads_as_a_person_writes() {
        assert_eq!(significant(-14.464491844177246, 6), "-14.4645");
        assert_eq!(significant(-1.0, 6), "-1");
        assert_eq!(significant(939618268605.5114, 6), "9.39618e11");
        assert_eq!(significant(0.000123456789, 6), "0.000123457");
        assert_eq!(significant(378.1984, 3), "378");
        assert_eq!(significant(0.0, 6), "0");
        assert_eq!(significant(f64::INFINITY, 6), "inf");
        assert_eq!(significant(2.5e-9, 3), "2.5e-9");
    }
}
