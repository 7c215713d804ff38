//! Reading back an ONNX model of a law that is not a network (the Riccati
//! controller, a formula law): the law from the model's own description,
//! its `law` metadata, in the names of its inputs and outputs.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::DMatrix;
use serde_json::Value as Json;

use super::read::{ImportedPolicy, bad, pairs};
use crate::foundation::compute::{Compute, Precision};
use crate::foundation::error::Result;
use crate::io::onnx::OnnxFile;
use crate::iteration::closed_loop::{Law, LinearFeedback};
use crate::problem::plant::FormulaLaw;

/// The Riccati controller or formula law an ONNX model describes (its
/// `law` metadata), in the precision it was built in.
pub(super) fn law_of(
    path: &Path,
    model: &OnnxFile,
    compute_for: impl Fn(Precision) -> Compute,
) -> Result<ImportedPolicy> {
    let entry = |key: &str| -> Result<Json> {
        let text = model
            .metadata
            .get(key)
            .ok_or_else(|| bad(path, format!("metadata `{key}` missing")))?;
        serde_json::from_str(text).map_err(|e| bad(path, format!("metadata `{key}`: {e}")))
    };
    let field = |json: &Json, key: &str| -> Result<Json> {
        match &json[key] {
            Json::Null if key != "saturation" => {
                Err(bad(path, format!("metadata `law.{key}` missing")))
            }
            value => Ok(value.clone()),
        }
    };
    fn parse<T: serde::de::DeserializeOwned>(path: &Path, key: &str, json: Json) -> Result<T> {
        serde_json::from_value(json).map_err(|e| bad(path, format!("metadata `{key}`: {e}")))
    }
    let inputs =
        pairs(&entry("inputs")?).ok_or_else(|| bad(path, "metadata `inputs` malformed"))?;
    let outputs =
        pairs(&entry("outputs")?).ok_or_else(|| bad(path, "metadata `outputs` malformed"))?;
    let precision = match model.metadata.get("trained_precision").map(String::as_str) {
        Some("f32") => Precision::F32,
        _ => Precision::F64,
    };
    let compute = compute_for(precision);
    let law = entry("law")?;
    let (n, m) = (inputs.len(), outputs.len());
    let law = match law["kind"].as_str() {
        Some("riccati") => {
            let rows: Vec<Vec<f64>> = parse(path, "law.K", field(&law, "K")?)?;
            if rows.len() != m || rows.iter().any(|r| r.len() != n) {
                return Err(bad(path, format!("metadata `law.K`: expected {m} x {n}")));
            }
            let gain = DMatrix::from_row_iterator(m, n, rows.concat());
            let state: Vec<f64> = parse(path, "law.state", field(&law, "state")?)?;
            let control: Vec<f64> = parse(path, "law.control", field(&law, "control")?)?;
            let saturation: Option<Vec<f64>> =
                parse(path, "law.saturation", field(&law, "saturation")?)?;
            Law::Riccati(LinearFeedback::new(
                gain, &state, control, saturation, &compute,
            ))
        }
        Some("formula") => {
            let text: String = parse(path, "law.formulas", field(&law, "formulas")?)?;
            let parameters: BTreeMap<String, f64> = match &law["parameters"] {
                Json::Null => BTreeMap::new(),
                p => parse(path, "law.parameters", p.clone())?,
            };
            let names = |list: &[(String, String)]| list.iter().map(|(n, _)| n.clone()).collect();
            let (states, controls): (Vec<String>, Vec<String>) = (names(&inputs), names(&outputs));
            Law::Formula(
                FormulaLaw::compile(&text, &states, &parameters, &controls)
                    .map_err(|e| bad(path, format!("metadata `law.formulas`: {e}")))?,
            )
        }
        other => {
            return Err(bad(
                path,
                format!(
                    "metadata `law.kind` {other:?}: expected a trained law, `riccati` or `formula`"
                ),
            ));
        }
    };
    Ok(ImportedPolicy {
        law,
        inputs,
        outputs,
        precision,
    })
}
