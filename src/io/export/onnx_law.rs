//! Reading back an ONNX model of a law that is not a network (the Riccati
//! controller, a formula law): the law from the model's own description,
//! its `law` metadata, in the names of its inputs and outputs.

use std::path::Path;

use nalgebra::DMatrix;
use serde::de::DeserializeOwned;

use super::document::{Named, pairs};
use super::read::{ImportedPolicy, bad};
use crate::foundation::compute::{Compute, Precision};
use crate::foundation::error::Result;
use crate::io::onnx::{LawDescription, OnnxFile};
use crate::iteration::closed_loop::{Law, LinearFeedback};
use crate::problem::plant::FormulaLaw;

/// The Riccati controller or formula law an ONNX model describes (its
/// `law` metadata), in the precision it was built in.
pub(super) fn law_of(
    path: &Path,
    model: &OnnxFile,
    compute_for: impl Fn(Precision) -> Compute,
) -> Result<ImportedPolicy> {
    fn entry<T: DeserializeOwned>(path: &Path, model: &OnnxFile, key: &str) -> Result<T> {
        let text = model
            .metadata
            .get(key)
            .ok_or_else(|| bad(path, format!("metadata `{key}` missing")))?;
        serde_json::from_str(text).map_err(|e| bad(path, format!("metadata `{key}`: {e}")))
    }
    let inputs = pairs(entry::<Vec<Named>>(path, model, "inputs")?);
    let outputs = pairs(entry::<Vec<Named>>(path, model, "outputs")?);
    let precision = match model.metadata.get("trained_precision").map(String::as_str) {
        Some("f32") => Precision::F32,
        _ => Precision::F64,
    };
    let compute = compute_for(precision);
    let (n, m) = (inputs.len(), outputs.len());
    let law = match entry(path, model, "law")? {
        LawDescription::Riccati(law) => {
            if law.k.len() != m || law.k.iter().any(|r| r.len() != n) {
                return Err(bad(path, format!("metadata `law.K`: expected {m} x {n}")));
            }
            let gain = DMatrix::from_row_iterator(m, n, law.k.concat());
            Law::Riccati(LinearFeedback::new(
                gain,
                &law.state,
                law.control,
                law.saturation,
                &compute,
            ))
        }
        LawDescription::Formula(law) => {
            let names = |list: &[(String, String)]| list.iter().map(|(n, _)| n.clone()).collect();
            let (states, controls): (Vec<String>, Vec<String>) = (names(&inputs), names(&outputs));
            Law::Formula(
                FormulaLaw::compile(&law.formulas, &states, &law.parameters, &controls)
                    .map_err(|e| bad(path, format!("metadata `law.formulas`: {e}")))?,
            )
        }
        _ => {
            return Err(bad(
                path,
                "metadata `law`: a trained law's kind, but the model lacks its export document (`tpi`); expected `riccati` or `formula`",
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
