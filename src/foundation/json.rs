//! The JSON files tpi writes: their keys sorted whatever the order of a
//! type's fields ([`sorted`]), and, as JSON has no NaN or infinity (`serde_json`
//! writes a non-finite number as `null`), such a `null` read back as NaN
//! through `#[serde(deserialize_with = "nan_if_null")]` on the field (a
//! diverged run's `summary.json`, say).

use serde::Serialize;
use serde::de::{Deserialize, DeserializeOwned, Deserializer};

/// `document` as tpi writes it: a `serde_json::Value`, whose maps sort
/// their keys, so a field's place in its type does not change the bytes of
/// the file.
pub fn sorted(document: &impl Serialize) -> serde_json::Value {
    serde_json::to_value(document).expect("a document serialises")
}

/// A number, or numbers, that JSON may hold as `null`.
pub trait Nullable: Sized {
    /// The same shape with `Option<f64>` for each number.
    type Raw: DeserializeOwned;

    /// `None` as NaN.
    fn from_raw(raw: Self::Raw) -> Self;
}

impl Nullable for f64 {
    type Raw = Option<f64>;

    fn from_raw(raw: Self::Raw) -> Self {
        raw.unwrap_or(f64::NAN)
    }
}

impl Nullable for Vec<f64> {
    type Raw = Vec<Option<f64>>;

    fn from_raw(raw: Self::Raw) -> Self {
        raw.into_iter().map(f64::from_raw).collect()
    }
}

impl Nullable for [f64; 2] {
    type Raw = [Option<f64>; 2];

    fn from_raw(raw: Self::Raw) -> Self {
        raw.map(f64::from_raw)
    }
}

impl Nullable for [f64; 3] {
    type Raw = [Option<f64>; 3];

    fn from_raw(raw: Self::Raw) -> Self {
        raw.map(f64::from_raw)
    }
}

impl Nullable for Option<[f64; 2]> {
    type Raw = Option<[Option<f64>; 2]>;

    fn from_raw(raw: Self::Raw) -> Self {
        raw.map(<[f64; 2]>::from_raw)
    }
}

/// Read a [`Nullable`] field, `null` as NaN.
pub fn nan_if_null<'de, D: Deserializer<'de>, T: Nullable>(d: D) -> Result<T, D::Error> {
    T::Raw::deserialize(d).map(T::from_raw)
}

#[cfg(test)]
mod tests {
    use serde::{Deserialize, Serialize};

    use super::nan_if_null;

    #[derive(Debug, Serialize, Deserialize)]
    struct Record {
        #[serde(deserialize_with = "nan_if_null")]
        x: f64,
        #[serde(deserialize_with = "nan_if_null")]
        v: Vec<f64>,
        #[serde(deserialize_with = "nan_if_null")]
        pair: Option<[f64; 2]>,
    }

    #[test]
    fn a_non_finite_number_written_reads_back_as_nan() {
        let written = Record {
            x: f64::INFINITY,
            v: vec![1.5, f64::NAN],
            pair: Some([f64::NAN, 2.0]),
        };
        let text = serde_json::to_string(&written).unwrap();
        assert_eq!(text, r#"{"x":null,"v":[1.5,null],"pair":[null,2.0]}"#);
        let read: Record = serde_json::from_str(&text).unwrap();
        assert!(read.x.is_nan() && read.v[1].is_nan() && read.v[0] == 1.5);
        assert_eq!(read.pair.map(|p| (p[0].is_nan(), p[1])), Some((true, 2.0)));
    }
}
